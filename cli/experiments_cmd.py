"""``idenet experiments``: the paper's comparison and ablation tables under a stated CPU budget."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated

import typer

from ._exit import user_errors
from ._options import DEFAULT_CACHE, CacheOption, check_folder_output, check_report, check_writable

DEFAULT_OUT = Path("docs/RESULTS.md")
DEFAULT_WORK = Path("runs/experiments")


def experiments(
    data: CacheOption = DEFAULT_CACHE,
    out: Annotated[
        Path,
        typer.Option(
            "--out",
            "-o",
            help="Markdown report: its experiments section is (re)written, the rest kept; numbers beside it as .json.",
        ),
    ] = DEFAULT_OUT,
    epochs: Annotated[int, typer.Option("--epochs", min=1, help="Epochs per run.")] = 3,
    max_train: Annotated[
        int, typer.Option("--max-train", min=1, help="Training pairs per run (seeded subsample).")
    ] = 1000,
    max_val: Annotated[int, typer.Option("--max-val", min=1, help="Validation pairs per run (epoch selection).")] = 300,
    max_test: Annotated[
        int | None,
        typer.Option("--max-test", min=1, help="Test pairs per run (seeded subsample); default the whole test split."),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", min=0)] = 0,
    work: Annotated[Path, typer.Option("--work", help="Folder for the runs' checkpoints.")] = DEFAULT_WORK,
) -> None:
    """ST-Block x setting x scenario grid, preprocessing and multi-task ablations, type shares.

    Example:

    \b
      idenet experiments --data cache/labels --out docs/RESULTS.md --epochs 3
    """
    from idenet_train.cache import resolve_cache
    from idenet_train.experiments import Budget, run_experiments

    with user_errors():
        cache = resolve_cache(data)
        check_report(out, "--out")  # before hours of runs
        check_writable(out.with_suffix(".json"), "the numbers beside --out:", (".json",))
        check_folder_output(work, "--work")
    command = "idenet " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    with user_errors():
        results = run_experiments(
            cache,
            out,
            Budget(epochs, max_train, max_val, max_test, seed),
            command,
            work,
            log=lambda msg: typer.echo(msg, err=True),
        )
    typer.echo(f"{len(results['runs'])} runs in {results['wall_seconds'] / 60:.1f} min -> {out}")


def register(app: typer.Typer) -> None:
    app.command("experiments")(experiments)
