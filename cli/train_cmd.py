"""``idenet train``: multi-task training on the label cache, best checkpoint by validation."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from ._exit import fail, user_errors
from ._options import DEFAULT_CACHE, CacheOption


def train(
    out: Annotated[
        Path,
        typer.Option(
            "--out", "-o", help="Run folder: metrics.jsonl, best.pt, last.pt; a new one (or --resume, --finalize)."
        ),
    ],
    data: CacheOption = DEFAULT_CACHE,
    scenario: Annotated[
        list[str] | None,
        typer.Option(
            "--scenario", "-s", help="Scenario (full or short name, e.g. FT); repeat for several; default all cached."
        ),
    ] = None,
    config: Annotated[
        str | None, typer.Option("--config", "-c", help="Preset of a new run: small (CPU, default) or paper.")
    ] = None,
    epochs: Annotated[int | None, typer.Option("--epochs", min=1, help="Override the preset's epochs.")] = None,
    seed: Annotated[int | None, typer.Option("--seed", min=0, help="Override the preset's seed.")] = None,
    resume: Annotated[bool, typer.Option("--resume", help="Continue from OUT/last.pt.")] = False,
    init: Annotated[
        Path | None,
        typer.Option("--init", help="Fine-tune this checkpoint (its model, weights and scales)."),
    ] = None,
    types_only: Annotated[
        bool,
        typer.Option(
            "--types-only",
            help="With --init: train only a fresh what head of the preset's kind (and the trajectory predictor); "
            "the init's whether and when stay as they are.",
        ),
    ] = False,
    lr: Annotated[float | None, typer.Option("--lr", min=0.0, help="Override the preset's peak learning rate.")] = None,
    max_len: Annotated[
        int | None, typer.Option("--max-len", min=10, help="Override the preset's training crop (steps).")
    ] = None,
    without: Annotated[
        list[str] | None,
        typer.Option(
            "--without",
            help="Train without this input beyond the paper's (relative, ahead, path, window, stop; path also "
            "drops window); repeat for several. For the model card's input ablation.",
        ),
    ] = None,
    hidden: Annotated[
        int | None,
        typer.Option(
            "--hidden",
            min=4,
            help="Override the preset's hidden size (a multiple of its attention heads) for a new model.",
        ),
    ] = None,
    finalize: Annotated[
        bool,
        typer.Option(
            "--finalize",
            help="Only finish OUT/best.pt of a run stopped early: when offset, calibration and type names.",
        ),
    ] = False,
) -> None:
    """Train IDE-Net on the training recordings and select on the validation recordings.

    Example:

    \b
      idenet train --data cache/labels --config small --out runs/small
    """
    from idenet_infer.layout import short_name
    from idenet_train.cache import load_split, resolve_cache, resolve_scenarios
    from idenet_train.train import RUN_FILES, data_info, preset
    from idenet_train.train import train as run_training

    for flag, what, asked in (("--without", "inputs", without), ("--hidden", "width", hidden)):
        for option, given in (("--init", init is not None), ("--resume", resume), ("--finalize", finalize)):
            if asked and given:
                fail(f"{flag} sets the {what} of a new model; {option} keeps its checkpoint's {what}")
    from ._options import check_folder_output

    with user_errors():
        check_folder_output(out, "--out")
    recorded = _recorded_run(out, resume, finalize) if (resume or finalize) else None
    held = ", ".join(name for name in RUN_FILES if (out / name).exists())
    if held and not (resume or finalize):  # a forgotten --resume would overwrite hours of training
        if (out / "last.pt").is_file():
            fail(f"--out {out} already holds a training run ({held}): continue it with --resume, or train elsewhere")
        fail(f"--out {out} holds a run stopped before its last.pt ({held}): remove it, or train elsewhere")
    if lr is not None and not (math.isfinite(lr) and lr > 0):
        fail(f"--lr {lr}: the learning rate must be a positive finite number")
    with user_errors():
        cache = resolve_cache(data)
        names = resolve_scenarios(cache, scenario)
    if recorded is not None:  # the run's own settings; a flag may repeat them, and --epochs extend a resumed run
        cfg, names = _settings_of(recorded, names if scenario else None, names, config, lr, max_len, seed, types_only)
        cfg = replace(cfg, epochs=epochs or cfg.epochs)
    else:
        with user_errors():
            cfg = preset(config or "small")
            if without:
                cfg = replace(cfg, model=without_inputs(cfg.model, without))
            if hidden is not None:
                cfg = replace(cfg, model=replace(cfg.model, hidden=hidden))
        cfg = replace(
            cfg,
            epochs=epochs or cfg.epochs,
            seed=cfg.seed if seed is None else seed,
            lr=cfg.lr if lr is None else lr,
            max_len=max_len or cfg.max_len,
            types_only=types_only,
        )
        if types_only and init is None:
            fail("--types-only trains on top of a model: pass --init CHECKPOINT")
    with user_errors():
        train_set, val_set = load_split(cache, names, "train"), load_split(cache, names, "val")
    if finalize:
        _finalize(out, recorded, train_set, val_set, cfg)
        return
    info = data_info(cache, names, train_set, val_set)
    typer.echo(
        f"train {len(train_set)} pairs, val {len(val_set)} pairs, scenarios {', '.join(map(short_name, names))}",
        err=True,
    )
    start = None
    if init is not None:
        from idenet_train.checkpoint import load_checkpoint

        if not init.is_file():
            fail(f"--init: {init} does not exist")
        with user_errors():
            start = load_checkpoint(init).model
        info["init"] = str(init)
    if recorded is not None and resume:
        started_from = recorded.data.get("init")
        if not (out / "best.pt").is_file():  # saved before last.pt every epoch: removed since
            fail(f"--resume: {out / 'best.pt'} does not exist (the run's best epoch so far)")
        if init is not None and not recorded.started_from(init):
            # the weights continue from last.pt: an --init of another start would be recorded, not used
            fail(f"--resume continues the run in {out}, started from {started_from or 'scratch'}, not --init {init}")
        info.pop("init", None)
        if started_from is not None:
            info["init"] = started_from
    result = run_training(train_set, val_set, cfg, out, resume=resume, data_info=info, init=start)
    val = result.best.metrics["val"]
    typer.echo(
        f"best epoch {result.best_epoch}: val whether acc {_figure(val['whether_acc'])}, "
        f"when IoU@0.6 acc {_figure(val['when_iou_acc'])}; types {result.best.type_names}; "
        f"{result.seconds / 60:.1f} min -> {out / 'best.pt'}"
    )


def _figure(value: float | None) -> str:
    """A validation figure to three places; ``n/a`` where there was nothing to score (no positive pair)."""
    return "n/a" if value is None else f"{value:.3f}"


def _recorded_run(out: Path, resume: bool, finalize: bool):
    """The checkpoint whose settings ``--resume`` (``last.pt``) or ``--finalize`` (``best.pt``) continue; a
    missing or damaged one is one error line now, not a traceback from inside the training."""
    from idenet_train.checkpoint import load_checkpoint

    flag, path = ("--resume", out / "last.pt") if resume else ("--finalize", out / "best.pt")
    if not path.is_file():
        fail(f"{flag}: {path} does not exist")
    with user_errors():
        return load_checkpoint(path)


def _settings_of(recorded, names, cached, config, lr, max_len, seed, types_only):
    """The training config and scenarios a run recorded (``names`` the ones asked for, None when not asked;
    ``cached`` all of the cache's), refusing a flag that contradicts them: resuming or finalizing with
    another preset, rate, crop, seed, kind of run or scenarios would mix two runs in one."""
    from idenet_train.train import TrainConfig

    cfg = TrainConfig.from_dict(recorded.train_config)
    scenarios = recorded.scenarios
    if config is not None:
        fail("--config sets a new run's preset; a resumed or finalized run keeps its own")
    asked = {"--lr": (lr, cfg.lr), "--max-len": (max_len, cfg.max_len), "--seed": (seed, cfg.seed)}
    asked["--types-only"] = (True if types_only else None, cfg.types_only)
    for flag, (value, own) in asked.items():
        if value is not None and value != own:
            fail(f"{flag} {value}: the run in the folder was trained with {own}")
    if names is not None and not recorded.trained_on(names):
        from idenet_infer.layout import short_name

        own = ", ".join(map(short_name, scenarios)) or "none recorded"
        fail(f"--scenario {', '.join(map(short_name, names))}: the run in the folder was trained on {own}")
    return cfg, scenarios or cached  # a checkpoint from before scenarios were recorded: the cache's


def _finalize(out: Path, ckpt, train_set, val_set, cfg) -> None:
    """``--finalize``: the end of a training run, on the run's best checkpoint ``ckpt`` (``out/best.pt``, read
    and checked by :func:`_recorded_run`) as it stands."""
    from idenet_train.checkpoint import save_checkpoint
    from idenet_train.train import finalize

    path = out / "best.pt"
    best = finalize(ckpt, train_set, val_set, cfg)
    best.metrics.setdefault("best_epoch", best.metrics.get("epoch"))
    save_checkpoint(path, best)
    val = best.metrics["val"]["every_pair"]
    typer.echo(
        f"finalized {path}: val every-pair F1 {_figure(val['f1'])}, when {_figure(val['when_iou_acc'])}; "
        f"types {best.type_names}"
    )


def without_inputs(model, names: list[str]):
    """``model`` (a ModelConfig) with the named extra inputs (``model.EXTRA_INPUTS`` values) turned off;
    without the path features the window features, which read them, go too."""
    from idenet_train.model import EXTRA_INPUTS

    flags = {name: flag for flag, name in EXTRA_INPUTS.items()}
    unknown = [n for n in names if n not in flags]
    if unknown:
        raise ValueError(f"--without: unknown input {unknown[0]!r}; choose from {', '.join(flags)}")
    off = {flags[n]: False for n in names}
    if "path" in names:
        off["window_features"] = False
    return replace(model, **off)


def register(app: typer.Typer) -> None:
    app.command("train")(train)
