"""``idenet evaluate``: a checkpoint's metrics on one split, or the no-learning baselines beside it.

Without ``--baselines``: the paper's balanced figures, every-pair precision/recall/F1, type shares on
train and SPLIT, rotation and mirror agreement, whether accuracy by pair length and the calibration bins.
With ``--baselines``: one table of the map-free methods of :mod:`idenet_train.baselines` and the network
(when a checkpoint is given), every pair and balanced, plus the network's calibration and agreements.
"""

from __future__ import annotations

import json
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated

import typer

from ._exit import fail, user_errors
from ._options import DEFAULT_CACHE, CacheOption

#: Table rows, in order, with the names reports give them.
METHOD_NAMES = {
    "rules_no_map": "rules without a map (TTC rule)",
    "window_input": "window input < 3 s",
    "standstill": "standstill heuristic + window input",
    "network": "network",
}


def evaluate(
    checkpoint: Annotated[Path | None, typer.Argument(help="IDE-Net checkpoint (.pt); optional with --baselines.")] = (
        None
    ),
    data: CacheOption = DEFAULT_CACHE,
    scenario: Annotated[
        list[str] | None,
        typer.Option("--scenario", "-s", help="Scenario(s), full or short name; default all cached."),
    ] = None,
    split: Annotated[str, typer.Option("--split", help="train, val or test.")] = "test",
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write the metrics to this JSON file.")] = None,
    seed: Annotated[
        int, typer.Option("--seed", min=0, help="Seed of the random rotations and the balanced subset.")
    ] = 0,
    baselines: Annotated[
        bool, typer.Option("--baselines", help="Score the no-learning baselines beside the network, every pair.")
    ] = False,
    results: Annotated[
        Path | None,
        typer.Option(
            "--results",
            help="With --baselines: also write the table as a section of this markdown file "
            "(docs/RESULTS.md), replacing that section if it is there.",
        ),
    ] = None,
    refit: Annotated[
        bool,
        typer.Option(
            "--refit",
            help="With --baselines: fit the standstill heuristic on these scenarios' training recordings "
            "(default: the constants fitted on all five, idenet_train.baselines.FITTED).",
        ),
    ] = False,
) -> None:
    """Score CHECKPOINT on the recordings of SPLIT (every co-present pair and the paper's balanced subset).

    Without --baselines it also runs the network twice over every training pair for the type shares beside
    SPLIT's (minutes on a CPU; a progress bar on a terminal).

    Examples:

    \b
      idenet evaluate models/idenet.pt --data cache/labels --split test --json test.json
      idenet evaluate runs/v2/best.pt --data cache/labels --split val --baselines --json val.json
    """
    from idenet_train.cache import load_split, resolve_cache, resolve_scenarios
    from idenet_train.checkpoint import load_checkpoint
    from idenet_train.dataset import cache_files

    if split not in ("train", "val", "test"):
        fail(f"--split must be train, val or test, not {split!r}")
    if checkpoint is None and not baselines:
        fail("give a checkpoint, or --baselines for the baselines alone")
    if (refit or results is not None) and not baselines:
        fail("--refit and --results go with --baselines")
    from ._options import check_not_input, check_report, check_writable

    with user_errors():  # outputs found fit before the minutes of scoring
        if json_out is not None:
            check_writable(json_out, "--json", (".json",), make_folder=True)
            check_not_input(json_out, "--json", [checkpoint])
        if results is not None:
            check_report(results, "--results")
        ckpt = load_checkpoint(checkpoint) if checkpoint is not None else None
        cache = resolve_cache(data)
        names = resolve_scenarios(cache, scenario)
        # the training pairs give the type shares beside the split's; a cache of test recordings alone has none
        with_train = not baselines and bool(cache_files(cache, names, "train"))
        splits = list(dict.fromkeys((["train"] if with_train else []) + [split]))
        sets = {s: load_split(cache, names, s) for s in splits}
    loaded = ", ".join(f"{len(samples):,} {s} pairs" for s, samples in sets.items())
    typer.echo(f"scoring {loaded} of {len(names)} scenario(s) from {cache}", err=True)
    result = {"checkpoint": None if checkpoint is None else str(checkpoint), "scenarios": names, "split": split}
    if baselines:
        result["baselines"] = _baselines(sets[split], ckpt, cache, names, refit, seed)
        table = baseline_markdown(result["baselines"], split)
        typer.echo(table)
        typer.echo(format_extras(result["baselines"]["network"]))
        if results is not None:
            from idenet_infer.files import write_results_section

            command = "idenet " + " ".join(shlex.quote(a) for a in sys.argv[1:])
            text = f"Baselines and the network, every pair of the {split} recordings (`{command}`):\n\n{table}"
            write_results_section(results, f"baselines-{split}", text)
    else:
        from idenet_train.evaluate import evaluate as run_evaluation
        from idenet_train.evaluate import named_shares, predict, robustness

        from ._terminal import counting

        result.update({"type_names": ckpt.type_names, "when_offset": ckpt.config.when_offset})
        preds = {}  # one pass of the network per split, shared by the metrics and the robustness checks
        for name, samples in sets.items():
            typer.echo(f"running the network over the {len(samples):,} {name} pairs ...", err=True)
            with counting(f"{name}: the network") as progress:
                preds[name] = predict(ckpt.model, samples, progress=progress)
            with counting(f"{name}: the network on rotated pairs") as progress:
                metrics = run_evaluation(ckpt.model, samples, seed=seed, preds=preds[name], progress=progress)
            metrics["type_shares_named"] = named_shares(metrics, ckpt.type_names)
            result[name] = metrics
        result[split].update(robustness(ckpt.model, sets[split], preds[split]))
        typer.echo(format_report(result, split))
        typer.echo(format_extras(result[split]))
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        from idenet_infer.files import atomic_write

        with atomic_write(json_out, "w") as fh:
            fh.write(json.dumps(result, indent=2) + "\n")


def _baselines(samples, ckpt, cache: Path, names: list[str], refit: bool, seed: int) -> dict:
    import torch

    from idenet_train.baselines import FITTED, baseline_table, fit_on_cache

    torch.set_num_threads(1)
    say = lambda msg: typer.echo(msg, err=True)  # noqa: E731
    params, fit = FITTED, None
    if refit:
        say("fitting the standstill heuristic on the training recordings ...")
        params, fit = fit_on_cache(cache, names)
    table = baseline_table(samples, ckpt, params, seed=seed, log=say)
    table["standstill_fit"] = fit
    return table


def format_report(result: dict, split: str) -> str:
    m, train = result[split], result.get("train")
    e = m["every_pair"]
    lines = [
        f"{split}: {m['n_labelled']} labelled pairs, {m['n_positive']} positives (balanced subset)",
        f"  whether accuracy          {_f(m['whether_acc'])}",
        f"  when IoU@0.6 accuracy     {_f(m['when_iou_acc'])}   (mean IoU {_f(m['when_mean_iou'])})",
        f"    window = longest run of p_when > 0.5; when logit offset {result['when_offset']:+.3f} (from validation)",
        f"  every pair: precision {_f(e['precision'])}, recall {_f(e['recall'])}, F1 {_f(e['f1'])}, "
        f"when IoU@0.6 accuracy {_f(e['when_iou_acc'])}",
        "    F1 per scenario: " + ", ".join(f"{_short(s)} {_f(v['f1'])}" for s, v in e["scenarios"].items()),
        f"  confident window steps    {_f(m['confident_share'])}   (top type prob > 0.9)",
        f"  rotation agreement        {_f(m['rotation_agreement'])}",
    ]
    if train is not None:
        lines.append("  type shares over window steps (train / " + split + "):")
        lines += [
            f"    {k:<10} {_f(train['type_shares_named'][k])} / {_f(v)}" for k, v in m["type_shares_named"].items()
        ]
    else:  # no training recordings in the cache
        lines.append(f"  type shares over window steps ({split}):")
        lines += [f"    {k:<10} {_f(v)}" for k, v in m["type_shares_named"].items()]
    return "\n".join(lines)


def format_extras(extras: dict | None) -> str:
    """The network's mirror and rotation agreement, whether accuracy by pair length and calibration bins."""
    if extras is None:
        return ""
    mirror, cal = extras["mirror"], extras["calibration"]
    lines = [
        f"  mirror image (y -> -y): decisions agree {_f(mirror['decision_agreement'])}, windows "
        f"{_f(mirror['window_agreement'])}, window-step types {_f(mirror['type_agreement'])}",
        f"  rotation: window-step types agree {_f(extras.get('rotation_agreement'))}",
        "  whether accuracy by pair length (steps): "
        + ", ".join(f"{k} {_f(v['whether_acc'])} (n {v['n']})" for k, v in extras["length_bins"].items()),
        f"  calibration: ECE {_f(cal['ece'])}; bins (mean p -> positive rate, pairs):",
        *(f"    {p:.2f} -> {y:.3f}  ({n})" for p, y, n in cal["bins"]),
    ]
    return "\n".join(lines)


def markdown_row(cells: Sequence[str]) -> str:
    """One row of a markdown table."""
    return "| " + " | ".join(cells) + " |"


def markdown_head(head: Sequence[str]) -> str:
    """A markdown table's header row and the rule under it."""
    return markdown_row(head) + "\n|" + "---|" * len(head)


def baseline_markdown(table: dict, split: str) -> str:
    """The baseline table as markdown: one row per method (see the module docstring of idenet_train.baselines)."""
    methods = table["methods"]
    scenarios = list(next(iter(methods.values()))["every_pair"]["scenarios"])
    head = (
        ["method", "P", "R", "F1"]
        + [f"F1 {_short(s)}" for s in scenarios]
        + [
            "stop R / when",
            "TTC R / when",
            "both R / when",
            "when acc",
            "balanced whether / when",
            "whether acc 400+",
            "ECE",
        ]
    )
    rows = []
    for name, m in methods.items():
        e, b = m["every_pair"], m["balanced"]
        src = e["sources"]
        ece = e.get("calibration", {}).get("ece")
        rows.append(
            [METHOD_NAMES.get(name, name), _f(e["precision"]), _f(e["recall"]), f"**{_f(e['f1'])}**"]
            + [_f(e["scenarios"][s]["f1"]) for s in scenarios]
            + [f"{_f(src[k]['recall'])} / {_f(src[k]['when_iou_acc'])}" for k in ("stop", "ttc", "both")]
            + [_f(e["when_iou_acc"]), f"{_f(b['whether_acc'])} / {_f(b['when_iou_acc'])}"]
            + [_f(e["length_bins"]["400+"]["whether_acc"]), _f(ece)]
        )
    any_method = next(iter(methods.values()))["every_pair"]
    n_src = {k: v["n_positive"] for k, v in any_method["sources"].items()}
    params = ", ".join(f"{k} {v}" for k, v in table["standstill_params"].items())
    lines = [
        f"{split}: {table['n_pairs']} pairs ({any_method['n_labelled']} labelled, {any_method['n_positive']} "
        f"positive: {n_src['stop']} stop rule only, {n_src['ttc']} TTC rule only, {n_src['both']} both)",
        "",
        markdown_head(head),
        *map(markdown_row, rows),
        "",
        f"Standstill constants: {params}.",
    ]
    fit = table.get("standstill_fit")
    if fit:
        lines.append(
            f"Fitted on {fit['recordings']} training recordings ({fit['n_pairs']} pairs) of "
            f"{', '.join(map(_short, fit['scenarios']))}: F1 {_f(fit['f1'])} there."
        )
    return "\n".join(lines)


def _short(scenario: str) -> str:
    return scenario.split("_")[-1]


def _f(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def register(app: typer.Typer) -> None:
    app.command("evaluate")(evaluate)
