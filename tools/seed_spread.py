"""The same recipe trained with other seeds: how far the shipped model's figures move by chance alone.

Run from the repository root, after ``idenet train --data cache/labels --out runs/v3-seedN --seed N`` and
``idenet evaluate runs/v3-seedN/best.pt --data cache/labels --split test --baselines --json
runs/v3-seedN/test.json`` (and ``idenet type-check ... --json runs/v3-seedN/type_check.json``) for each seed::

    python tools/seed_spread.py --run shipped=models/idenet.pt:docs/test_metrics.json:docs/figures/type_check.json \\
        --run seed1=runs/v3-seed1/best.pt:runs/v3-seed1/test.json:runs/v3-seed1/type_check.json ...

Prints one markdown row per run: the validation figures the run was selected and finalized on (every-pair
F1 and when accuracy), then the test figures of the network row (every-pair P, R, F1, F1 per scenario,
stop-rule recall, when accuracy, balanced whether/when, ECE) and, where a type check is given, whether its
names agree across splits and the train/test type-share gap. A run whose checkpoint is not finalized (a
stopped run's best, or an average before ``idenet train --finalize``) has stale validation figures: a
note below the table names it. A file that is not what its place asks for (no
checkpoint, no JSON, a test JSON without ``--baselines``, another JSON for the type check) is one
``error:`` line naming it and what it lacks.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from idenet_cli.evaluate_cmd import markdown_head, markdown_row  # noqa: E402

from tools._cli import interruptible  # noqa: E402

HEAD = [
    "run",
    "val F1 / when",
    "P",
    "R",
    "F1",
    "F1 GL / MA / EP / FT / SR",
    "stop R",
    "when acc",
    "balanced whether / when",
    "ECE",
    "names agree / share gap",
]


class RunError(ValueError):
    """A run's file is not what its place in ``--run`` asks for; the message names the file and the fix."""


def read_json(path: Path) -> dict:
    """``path``'s JSON object (:class:`RunError` for a file that is not one)."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise RunError(f"{path}: not a JSON file (not UTF-8 text)") from None
    except json.JSONDecodeError as err:
        raise RunError(f"{path}: not a JSON file ({err.msg} at line {err.lineno})") from None
    if not isinstance(doc, dict):
        raise RunError(f"{path}: not a JSON object but a {type(doc).__name__}")
    return doc


def field(doc: dict, path: Path, keys: str, fix: str) -> object:
    """``doc[k1][k2]...`` for the dotted ``keys``, or :class:`RunError` naming the file, the first missing
    key and ``fix``."""
    value: object = doc
    for depth, key in enumerate(keys.split(".")):
        if not isinstance(value, dict) or key not in value:
            raise RunError(f"{path} has no {'.'.join(keys.split('.')[: depth + 1])}: {fix}")
        value = value[key]
    return value


def _num(value: object, digits: int = 3) -> str:
    """A figure for the table; n/a where there is none (an F1 without positives)."""
    return "n/a" if value is None else f"{value:.{digits}f}"


def validation(checkpoint: Path) -> tuple[dict, bool]:
    """The checkpoint's validation every-pair figures and whether it is finalized (a stopped run's best,
    or an average before ``--finalize``, has stale ones)."""
    from idenet_train.checkpoint import load_checkpoint
    from idenet_train.train import finalized

    ckpt = load_checkpoint(checkpoint)  # CheckpointError (a ValueError) names the file
    fix = "not a trained run's checkpoint (idenet train writes them)"
    val = field(ckpt.metrics, checkpoint, "val.every_pair", fix)
    for key in ("f1", "when_iou_acc"):
        field(val, checkpoint, key, fix)
    return val, finalized(ckpt)


def network_figures(test: Path) -> tuple[dict, dict]:
    """The test JSON's network row: its every-pair and balanced figures."""
    doc = read_json(test)
    run = f"run idenet evaluate CKPT --split test --baselines --json {test}"
    field(doc, test, "baselines", run)
    net = field(doc, test, "baselines.methods.network", f"evaluate with the checkpoint: {run}")
    for key in ("precision", "recall", "f1", "scenarios", "sources.stop.recall", "when_iou_acc", "calibration.ece"):
        field(net, test, f"every_pair.{key}", run)
    for key in ("whether_acc", "when_iou_acc"):
        field(net, test, f"balanced.{key}", run)
    return net["every_pair"], net["balanced"]


def type_figures(type_check: Path) -> str:
    """The type check's cell: whether the names agree across splits and the train/test share gap."""
    doc = read_json(type_check)
    run = f"give the JSON of idenet type-check CKPT --json {type_check}"
    return f"{field(doc, type_check, 'names.agree', run)} / {_num(field(doc, type_check, 'share_gap.gap', run))}"


def row(name: str, checkpoint: Path, test: Path, type_check: Path | None) -> tuple[list[str], bool]:
    """One run's cells (module docstring) and whether its checkpoint is finalized."""
    val, final = validation(checkpoint)
    e, b = network_figures(test)
    per = " / ".join(_num(e["scenarios"][s].get("f1")) for s in sorted(e["scenarios"]))  # GL, MA, EP, FT, SR
    types = "n/a" if type_check is None else type_figures(type_check)
    cells = [
        name,
        f"{_num(val['f1'])} / {_num(val['when_iou_acc'])}",
        _num(e["precision"]),
        _num(e["recall"]),
        f"**{_num(e['f1'])}**",
        per,
        _num(e["sources"]["stop"]["recall"]),
        _num(e["when_iou_acc"]),
        f"{_num(b['whether_acc'])} / {_num(b['when_iou_acc'])}",
        _num(e["calibration"]["ece"]),
        types,
    ]
    return cells, final


@interruptible()
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--run", action="append", required=True, metavar="NAME=CKPT:TEST_JSON[:TYPE_CHECK_JSON]", help="repeat"
    )
    args = parser.parse_args(argv)
    rows, stale = [], []
    for item in args.run:
        name, sep, paths = item.partition("=")
        parts = [Path(p) for p in paths.split(":")] if sep else []
        if len(parts) not in (2, 3) or not all(p.is_file() for p in parts):
            print(
                f"error: --run {item!r}: expected NAME=CKPT:TEST_JSON[:TYPE_CHECK_JSON] of existing files",
                file=sys.stderr,
            )
            return 1
        try:
            cells, final = row(name, parts[0], parts[1], parts[2] if len(parts) == 3 else None)
        except (ValueError, OSError) as err:  # RunError, CheckpointError: both name the file
            print(f"error: --run {name}: {err}", file=sys.stderr)
            return 1
        rows.append(cells)
        if not final:
            stale.append(f"{name} ({parts[0]})")
    print(markdown_head(HEAD))
    for r in rows:
        print(markdown_row(r))
    if stale:
        print()
        print(
            f"not finalized: {', '.join(stale)}; the validation figures of a run not finalized are stale "
            "until idenet train --finalize refits and rescores them"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
