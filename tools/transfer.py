"""Transfer runs, the paper's setting and our stand-in for unseen maps: train on four scenarios, test on the fifth.

Run from the repository root::

    python tools/transfer.py --data cache/labels --heldout GL --heldout MA --out runs/transfer \\
        --results docs/RESULTS.md [--epochs N] [--config small] [--checkpoint GL=runs/xfer-GL/best.pt]

For each held-out scenario X: the shipped model's two-stage recipe on the other four, each stage an
``idenet train --scenario <the other four>`` in its own process: ``--out OUT/X/stage1``, then ``--init
OUT/X/stage1/best.pt --epochs 5 --lr 1e-3 --seed 1 --out OUT/X`` (:class:`FineTune`; ``--finetune-epochs 0``
trains the first stage alone into OUT/X). Training is skipped where ``--checkpoint X=PATH`` names an existing
run or OUT/X/best.pt is a finished run's (a stopped run is resumed); a kept run trained on other
scenarios than the other four, or a given one that saw X, is refused, and the tables name the scenarios the
scored checkpoint was trained on; ``transfer.json`` records how it was trained. Then the standstill heuristic
fitted on the training recordings of the scenarios the scored checkpoint was trained on only (the other four,
unless a given one was trained on fewer), and :func:`idenet_train.baselines.baseline_table` on
every pair of X's ``--split`` recordings (``test``, or ``all`` of them: none was trained on). Writes
``OUT/X/transfer.json`` and, with ``--results``, one table per held-out scenario into the ``--section``
(default ``transfer``) of that markdown file (other sections untouched), and with more than one held-out
scenario a summary: every-pair F1 of each method per held-out scenario, and the network's margin over the best
map-free baseline. The heuristic's fit (4-10 min of grid search a scenario) is kept in
``OUT/X/standstill.json`` and reused while its inputs (cache, training recordings, grid) are the same.
``--recordings K`` first builds a subset cache (links to K recordings per scenario and split) in
OUT/cache: a quick check of the whole chain (``--recordings 1 --epochs 1``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from idenet_cli._options import check_folder_output, check_report  # noqa: E402
from idenet_cli.evaluate_cmd import (  # noqa: E402
    METHOD_NAMES,
    baseline_markdown,
    markdown_head,
    markdown_row,
)

from idenet_infer.files import atomic_write, write_results_section  # noqa: E402
from idenet_infer.layout import short_name  # noqa: E402
from idenet_train.baselines import StandstillParams  # noqa: E402
from idenet_train.cache import DataError, resolve_cache, resolve_scenarios  # noqa: E402
from idenet_train.evaluate import f1_score  # noqa: E402
from idenet_train.splits import split_of  # noqa: E402
from tools._cli import interruptible  # noqa: E402

#: What an interrupted run leaves: the child runs and the heuristic's fits write their files atomically.
KEPT = (
    "finished runs and heuristic fits under --out are kept (a stopped stage is resumed); "
    "rerun the same command to go on; --results was not written"
)


def subset_cache(cache: Path, out: Path, per_split: int) -> Path:
    """A cache of links to the first ``per_split`` recordings of every scenario and split of ``cache``."""
    for folder in sorted(p for p in cache.iterdir() if p.is_dir()):
        files = sorted(folder.glob("*.npz"))
        for split in ("train", "val", "test"):
            for f in [f for f in files if split_of(f.stem) == split][:per_split]:
                link = out / folder.name / f.name
                link.parent.mkdir(parents=True, exist_ok=True)
                if not link.exists():
                    link.symlink_to(f.resolve())
    return out


@dataclass(frozen=True)
class FineTune:
    """The shipped recipe's second stage (models/MODEL_CARD.md): the first stage's best checkpoint trained
    ``epochs`` more with the learning rate restarted at ``lr`` and another ``seed``; ``epochs`` 0 skips it."""

    epochs: int = 5
    lr: float = 1e-3
    seed: int = 1


def train_run(
    cache: Path,
    scenarios: list[str],
    out: Path,
    config: str,
    epochs: int | None,
    *,
    init: Path | None = None,
    lr: float | None = None,
    seed: int | None = None,
) -> None:
    """``idenet train`` on ``scenarios`` in a child process (its own memory, its progress on stderr); a run
    stopped in ``out`` is resumed from its ``last.pt`` (:func:`stopped_run`)."""
    args = ["train", "--data", str(cache), "--out", str(out)]
    # a resumed run keeps the preset it recorded (idenet train refuses --config with --resume)
    args += ["--resume"] if stopped_run(out, scenarios, init) else ["--config", config]
    args += [a for s in scenarios for a in ("--scenario", s)]
    for option, value in (("--epochs", epochs), ("--init", init), ("--lr", lr), ("--seed", seed)):
        if value is not None:
            args += [option, str(value)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    print("+ idenet " + " ".join(shlex.quote(a) for a in args), file=sys.stderr, flush=True)
    code = subprocess.call([sys.executable, "-c", "from idenet_cli.main import main; main()", *args], env=env)
    if code != 0:
        raise SystemExit(f"error: idenet train for {out} exited {code}")


def stopped_run(out: Path, scenarios: list[str], init: Path | None) -> bool:
    """Whether ``out`` holds a stopped run that this stage resumes: its ``last.pt`` trained on ``scenarios``
    and started from ``init`` (None: from scratch). :class:`DataError`, with what to do, for one that it
    cannot resume: unreadable, trained on other scenarios or from another start (another recipe), or run
    files without a ``last.pt``."""
    from idenet_train.checkpoint import load_checkpoint
    from idenet_train.train import RUN_FILES

    remove = "give another --out, or remove it to train again"
    if not (out / "last.pt").is_file():
        held = [name for name in RUN_FILES if (out / name).exists()]
        if held:
            raise DataError(f"{out}: a run stopped before its last.pt ({', '.join(held)}); {remove}")
        return False
    try:
        last = load_checkpoint(out / "last.pt")
    except ValueError as err:  # CheckpointError: the message names the file
        raise DataError(f"{err}; {remove}") from None
    if not last.trained_on(scenarios):
        raise DataError(
            f"{out}: a stopped run trained on {names_of(last.scenarios)}, not on {names_of(scenarios)}; {remove}"
        )
    if not last.started_from(init):
        started = last.data.get("init") or "scratch"
        raise DataError(f"{out}: a stopped run started from {started}, not from {init or 'scratch'}; {remove}")
    return True


def train_recipe(
    cache: Path, sources: list[str], run: Path, config: str, epochs: int | None, finetune: FineTune
) -> None:
    """The shipped recipe on ``sources`` into ``run``: the first stage (in ``run/stage1``, kept and reused
    when a second-stage run was stopped) and the fine-tune of its best checkpoint, or the first stage alone."""
    if finetune.epochs == 0:
        train_run(cache, sources, run, config, epochs)
        return
    stage1 = run / "stage1"
    if not finished(stage1 / "best.pt", sources):
        train_run(cache, sources, stage1, config, epochs)
    init, lr, seed = stage1 / "best.pt", finetune.lr, finetune.seed
    train_run(cache, sources, run, config, finetune.epochs, init=init, lr=lr, seed=seed)


def finished(checkpoint: Path, sources: list[str] | None = None) -> bool:
    """Whether ``checkpoint`` is a finished run's best (:func:`idenet_train.train.finalized`). A stopped run
    is resumed (:func:`train_run`), not fine-tuned from or scored. Given ``sources``, a finished run trained on other
    scenarios (another cache, another held-out scenario) is refused (:class:`DataError`), not reused."""
    from idenet_train.checkpoint import load_checkpoint
    from idenet_train.train import finalized

    if not checkpoint.is_file():
        return False
    ckpt = load_checkpoint(checkpoint)
    if not finalized(ckpt):
        return False
    if sources is not None and not ckpt.trained_on(sources):
        raise DataError(
            f"{checkpoint}: a finished run trained on {names_of(ckpt.scenarios)}, not on "
            f"{names_of(sources)}; give another --out, or remove it to train again"
        )
    return True


def names_of(scenarios: list[str]) -> str:
    """``GL, MA`` for the scenarios' full names; ``no recorded scenarios`` for none."""
    return ", ".join(map(short_name, scenarios)) if scenarios else "no recorded scenarios"


def given_checkpoint(item: str, path: Path, target: str) -> list[str]:
    """Check a ``--checkpoint X=PATH`` before any work: a finished IDE-Net run (:class:`CheckpointError`,
    a ``ValueError``, otherwise) that records its training scenarios and never saw the held-out ``target``;
    returns those scenarios."""
    from idenet_train.checkpoint import CheckpointError, load_checkpoint
    from idenet_train.train import finalized

    try:
        ckpt = load_checkpoint(path)
    except CheckpointError as err:
        raise DataError(f"--checkpoint {item}: {err}") from None
    if not finalized(ckpt):
        raise DataError(
            f"--checkpoint {item}: a stopped run's best, not finalized (its thresholds and calibration are "
            "stale); finish it with idenet train --finalize"
        )
    scenarios = ckpt.scenarios
    if not scenarios:
        raise DataError(f"--checkpoint {item}: the checkpoint does not record the scenarios it was trained on")
    if target in scenarios:
        raise DataError(
            f"--checkpoint {item}: trained on {names_of(scenarios)}, the held-out {short_name(target)} among "
            "them; give a run trained without it"
        )
    return scenarios


def sources_of(cache: Path, target: str) -> list[str]:
    """The scenarios a transfer run for ``target`` trains on: every other one of the cache, refusing none
    (``idenet train`` without ``--scenario`` would train on the held-out scenario itself)."""
    sources = [s for s in resolve_scenarios(cache, None) if s != target]
    if not sources:
        raise DataError(
            f"--heldout {short_name(target)}: {cache} has no other scenario to train on; a transfer run needs "
            "at least two scenarios in the cache"
        )
    return sources


def check_heldout(cache: Path, target: str, out: Path, given: Path | None, split: str, finetune: FineTune) -> None:
    """What :func:`transfer` would find wrong only after minutes of training, found before any: no other
    scenario, no ``split`` recordings of ``target``, or a kept run in ``out`` (finished or stopped) it cannot
    use (:func:`finished`, :func:`stopped_run`)."""
    from idenet_train.dataset import cache_files

    sources = sources_of(cache, target)
    if not cache_files(cache, [target], None if split == "all" else split):
        raise DataError(f"no {split} recordings of {short_name(target)} in {cache}")
    if given is None:
        run = out / short_name(target)
        if finished(run / "best.pt", sources):
            return
        if not finetune.epochs:
            stopped_run(run, sources, None)
        elif not finished(run / "stage1" / "best.pt", sources):
            stopped_run(run / "stage1", sources, None)
        else:
            stopped_run(run, sources, run / "stage1" / "best.pt")


def recipe_of(checkpoint: Path) -> dict:
    """How the scored checkpoint was trained, for ``transfer.json``: its start (``--init``, none for a first
    stage) and its epochs, peak learning rate and seed."""
    from idenet_train.checkpoint import load_checkpoint

    ckpt = load_checkpoint(checkpoint)
    return {"init": ckpt.data.get("init")} | {k: ckpt.train_config.get(k) for k in ("epochs", "lr", "seed")}


def fit_inputs(cache: Path, sources: list[str]) -> dict:
    """What a standstill fit depends on: the cache, the training recordings of ``sources`` (name and size,
    so that regenerated labels or a larger ``--recordings`` subset refit) and the search grid."""
    from idenet_train.baselines import GRID
    from idenet_train.dataset import cache_files

    cache = Path(cache).resolve()
    files = sorted(f"{f.parent.name}/{f.name}:{f.stat().st_size}" for f in cache_files(cache, sources, "train"))
    grid = {k: list(v) for k, v in GRID.items()}
    return {"cache": str(cache), "scenarios": sorted(sources), "files": files, "grid": grid}


def standstill_fit(cache: Path, sources: list[str], run: Path) -> tuple[StandstillParams, dict]:
    """The standstill heuristic fitted on the training recordings of ``sources`` (4-10 min of grid search):
    read from ``run/standstill.json`` when that fit had the same :func:`fit_inputs`, else fitted and kept."""
    from idenet_train.baselines import fit_on_cache

    kept, inputs = run / "standstill.json", fit_inputs(cache, sources)
    if kept.is_file():
        record = json.loads(kept.read_text())
        if record.get("inputs") == inputs:
            print(f"standstill heuristic: the fit kept in {kept}", file=sys.stderr, flush=True)
            return StandstillParams(**record["params"]), record["fit"]
    names = ", ".join(map(short_name, sources))
    print(f"fitting the standstill heuristic on the training recordings of {names}", file=sys.stderr, flush=True)
    params, fit = fit_on_cache(cache, sources)
    run.mkdir(parents=True, exist_ok=True)
    with atomic_write(kept, "w") as fh:
        fh.write(json.dumps({"inputs": inputs, "params": params.to_dict(), "fit": fit}, indent=1) + "\n")
    return params, fit


def summary_markdown(tables: list[dict]) -> str:
    """Every-pair F1 of each method per held-out scenario, their mean (what one new map gives on average;
    its margin is the network's mean less the best baseline's mean), and pooled over the scenarios' pairs
    (each scored by the run that did not train on its scenario), with the network's margin over the best
    baseline of the row. A scenario without labelled pairs has no F1 (n/a) and no part in the mean."""
    methods = list(tables[0]["methods"])
    head = ["held out"] + [METHOD_NAMES.get(m, m) for m in methods] + ["network - best baseline"]
    counts = {m: [sum(t["methods"][m]["every_pair"][k] for t in tables) for k in ("tp", "fp", "fn")] for m in methods}
    scored = [(short_name(t["heldout"]), {m: t["methods"][m]["every_pair"]["f1"] for m in methods}) for t in tables]
    means = {}
    for m in methods:
        known = [f1[m] for _, f1 in scored if f1[m] is not None]
        means[m] = sum(known) / len(known) if known else None
    scored += [("mean of the scenarios", means), ("pooled", {m: f1_score(*c) for m, c in counts.items()})]
    rows = []
    for name, f1 in scored:
        baselines = [v for m, v in f1.items() if m != "network" and v is not None]
        margin = f1.get("network") is not None and baselines
        cells = ["n/a" if f1[m] is None else f"{f1[m]:.3f}" for m in methods]
        rows.append([name, *cells, f"{f1['network'] - max(baselines):+.3f}" if margin else "n/a"])
    return "\n".join([markdown_head(head), *map(markdown_row, rows)])


def transfer(
    cache: Path,
    heldout: str,
    out: Path,
    *,
    config: str = "small",
    epochs: int | None = None,
    checkpoint: Path | None = None,
    split: str = "test",
    seed: int = 0,
    finetune: FineTune = FineTune(),
) -> dict:
    """One transfer run (module docstring); returns the table with the run's description."""
    import torch

    from idenet_train.baselines import baseline_table
    from idenet_train.checkpoint import load_checkpoint
    from idenet_train.dataset import load_samples

    torch.set_num_threads(1)
    (target,) = resolve_scenarios(cache, [heldout])
    sources = sources_of(cache, target)
    run = out / short_name(target)
    if checkpoint is None:
        checkpoint = run / "best.pt"
        if not finished(checkpoint, sources):
            train_recipe(cache, sources, run, config, epochs, finetune)
        scored_on = load_checkpoint(checkpoint).scenarios
    else:
        scored_on = given_checkpoint(str(checkpoint), checkpoint, target)
    params, fit = standstill_fit(cache, scored_on, run)  # the baseline learns from what the network learnt from
    samples = load_samples(cache, [target], None if split == "all" else split)
    if len(samples) == 0:
        raise DataError(f"no {split} samples of {target} in {cache}")
    table = baseline_table(samples, checkpoint, params, seed=seed, log=lambda m: print(m, file=sys.stderr))
    table.update(
        {
            "standstill_fit": fit,
            "heldout": target,
            "trained_on": scored_on,  # the checkpoint's own scenarios
            "checkpoint": str(checkpoint),
            "recipe": recipe_of(checkpoint),
            "split": split,
        }
    )
    run.mkdir(parents=True, exist_ok=True)
    with atomic_write(run / "transfer.json", "w") as fh:
        fh.write(json.dumps(table, indent=1, default=float) + "\n")
    return table


def check_options(args: argparse.Namespace) -> None:
    """The option values, outputs and given checkpoints refused before any work (``ValueError``)."""
    if args.results is not None:
        check_report(args.results, "--results")
    check_folder_output(args.out, "--out")
    if args.epochs is not None and args.epochs < 1:
        raise ValueError(f"--epochs {args.epochs}: give 1 or more")
    if args.finetune_epochs < 0:
        raise ValueError(f"--finetune-epochs {args.finetune_epochs}: give 0 (the first stage alone) or more")
    if not (math.isfinite(args.finetune_lr) and args.finetune_lr > 0):
        raise ValueError(f"--finetune-lr {args.finetune_lr}: give a positive learning rate")
    if args.recordings is not None and args.recordings < 1:
        raise ValueError(f"--recordings {args.recordings}: give 1 or more recordings per scenario and split")


@interruptible(KEPT)
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, default=Path("cache/labels"), help="label cache (idenet label)")
    parser.add_argument("--heldout", action="append", required=True, help="held-out scenario (repeat), e.g. GL")
    parser.add_argument("--out", type=Path, default=Path("runs/transfer"), help="one run folder per held-out scenario")
    parser.add_argument("--config", default="small", help="idenet train --config")
    parser.add_argument("--epochs", type=int, default=None, help="idenet train --epochs (default: the preset's)")
    parser.add_argument("--split", default="test", choices=("test", "val", "all"), help="held-out recordings scored")
    parser.add_argument(
        "--checkpoint",
        action="append",
        default=[],
        metavar="X=PATH",
        help="use this run (a finished one, trained without X) for held-out scenario X instead of training one",
    )
    recipe = FineTune()
    parser.add_argument(
        "--finetune-epochs",
        type=int,
        default=recipe.epochs,
        help=f"second stage's epochs (default {recipe.epochs}, the shipped recipe; 0: the first stage only)",
    )
    parser.add_argument("--finetune-lr", type=float, default=recipe.lr, help="second stage's restarted peak rate")
    parser.add_argument("--finetune-seed", type=int, default=recipe.seed, help="second stage's seed")
    parser.add_argument("--results", type=Path, default=None, help="markdown file to write the tables into")
    parser.add_argument("--section", default="transfer", help="the --results section (its markers) to write")
    parser.add_argument("--title", default="Transfer to an unseen scenario", help="the section's heading")
    parser.add_argument("--recordings", type=int, default=None, help="subset cache: K recordings per scenario/split")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    finetune = FineTune(args.finetune_epochs, args.finetune_lr, args.finetune_seed)
    try:
        check_options(args)
        cache = resolve_cache(args.data)
        given = {}
        for item in args.checkpoint:
            name, sep, path = item.partition("=")
            if not sep or not Path(path).is_file():
                raise DataError(f"--checkpoint {item!r}: expected X=PATH of an existing checkpoint")
            target = resolve_scenarios(cache, [name])[0]
            given_checkpoint(item, Path(path), target)  # a foreign file or a run that saw X: refused now
            given[target] = Path(path)
        targets = [resolve_scenarios(cache, [h])[0] for h in args.heldout]
        for t in targets:
            sources_of(cache, t)
        if args.recordings is not None:
            cache = subset_cache(cache, args.out / "cache", args.recordings)
        for t in targets:
            check_heldout(cache, t, args.out, given.get(t), args.split, finetune)
        tables = [
            transfer(
                cache,
                t,
                args.out,
                config=args.config,
                epochs=args.epochs,
                checkpoint=given.get(t),
                split=args.split,
                seed=args.seed,
                finetune=finetune,
            )
            for t in targets
        ]
        given_args = argv if argv is not None else sys.argv[1:]
        command = "python tools/transfer.py " + " ".join(shlex.quote(a) for a in given_args)
        parts = [f"Transfer: train on four scenarios, every pair of the fifth's {args.split} recordings (`{command}`)."]
        for t in tables:
            title = f"held out {short_name(t['heldout'])}, trained on {names_of(t['trained_on'])}"
            parts.append(f"**{title}** ({t['checkpoint']})\n\n" + baseline_markdown(t, args.split))
        if len(tables) > 1:
            parts.insert(1, "Every-pair F1 by held-out scenario:\n\n" + summary_markdown(tables))
        text = "\n\n".join(parts)
        print(text)
        if args.results is not None:
            write_results_section(args.results, args.section, f"## {args.title}\n\n" + text)
    except (DataError, ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
