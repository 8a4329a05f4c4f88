"""The same recipe trained with other seeds: how far the shipped model's figures move by chance alone.

Run from the repository root, after ``idenet train --data cache/labels --out runs/v3-seedN --seed N`` and
``idenet evaluate runs/v3-seedN/best.pt --data cache/labels --split test --baselines --json
runs/v3-seedN/test.json`` (and ``idenet type-check ... --json runs/v3-seedN/type_check.json``) for each seed::

    python tools/seed_spread.py --run shipped=models/idenet.pt:docs/test_metrics.json:docs/figures/type_check.json \\
        --run seed1=runs/v3-seed1/best.pt:runs/v3-seed1/test.json:runs/v3-seed1/type_check.json ...

Prints one markdown row per run: the validation figures the run was selected and finalized on (every-pair
F1 and when accuracy), then the test figures of the network row (every-pair P, R, F1, F1 per scenario,
stop-rule recall, when accuracy, balanced whether/when, ECE) and, where a type check is given, whether its
names agree across splits and the train/test type-share gap.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from idenet_cli.evaluate_cmd import markdown_head, markdown_row  # noqa: E402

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


def row(name: str, checkpoint: Path, test: Path, type_check: Path | None) -> list[str]:
    """One run's cells (module docstring)."""
    from idenet_train.checkpoint import load_checkpoint

    val = load_checkpoint(checkpoint).metrics["val"]["every_pair"]
    net = json.loads(test.read_text())["baselines"]["methods"]["network"]
    e, b = net["every_pair"], net["balanced"]
    per = " / ".join(f"{e['scenarios'][s]['f1']:.3f}" for s in sorted(e["scenarios"]))  # GL, MA, EP, FT, SR
    types = "n/a"
    if type_check is not None:
        t = json.loads(type_check.read_text())
        types = f"{t['names']['agree']} / {t['share_gap']['gap']:.3f}"
    return [
        name,
        f"{val['f1']:.3f} / {val['when_iou_acc']:.3f}",
        f"{e['precision']:.3f}",
        f"{e['recall']:.3f}",
        f"**{e['f1']:.3f}**",
        per,
        f"{e['sources']['stop']['recall']:.3f}",
        f"{e['when_iou_acc']:.3f}",
        f"{b['whether_acc']:.3f} / {b['when_iou_acc']:.3f}",
        f"{e['calibration']['ece']:.3f}",
        types,
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--run", action="append", required=True, metavar="NAME=CKPT:TEST_JSON[:TYPE_CHECK_JSON]", help="repeat"
    )
    args = parser.parse_args(argv)
    rows = []
    for item in args.run:
        name, sep, paths = item.partition("=")
        parts = [Path(p) for p in paths.split(":")] if sep else []
        if len(parts) not in (2, 3) or not all(p.is_file() for p in parts):
            print(
                f"error: --run {item!r}: expected NAME=CKPT:TEST_JSON[:TYPE_CHECK_JSON] of existing files",
                file=sys.stderr,
            )
            return 1
        rows.append(row(name, parts[0], parts[1], parts[2] if len(parts) == 3 else None))
    print(markdown_head(HEAD))
    for r in rows:
        print(markdown_row(r))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
