"""``idenet analyze``: the paper's analysis figures for a checkpoint, from the label cache's test recordings.

Bad input (no checkpoint, no cache, no metrics log where one was asked for) ends with one ``error:`` line
and exit status 1 (`cli._exit`), never a traceback.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ._exit import fail, user_errors
from ._options import DEFAULT_CACHE, CacheOption


def analyze(
    checkpoint: Annotated[Path, typer.Argument(help="IDE-Net checkpoint (.pt).")],
    data: CacheOption = DEFAULT_CACHE,
    out: Annotated[Path, typer.Option("--out", "-o", help="Folder for the PNG figures.")] = Path("docs/figures"),
    run: Annotated[
        Path | None,
        typer.Option(
            "--run",
            help="Training run folder (or its metrics.jsonl) for the training curves; "
            "default: the metrics.jsonl beside the checkpoint.",
        ),
    ] = None,
    max_tsne: Annotated[int, typer.Option("--max-tsne", min=10, help="Steps embedded by t-SNE (subsampled).")] = 3000,
    max_train_pairs: Annotated[
        int, typer.Option("--max-train-pairs", min=1, help="Train pairs used for the train shares (seeded subsample).")
    ] = 8000,
    max_test_pairs: Annotated[
        int | None, typer.Option("--max-test-pairs", min=1, help="Test pairs analysed (seeded subsample); default all.")
    ] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the subsampling and of t-SNE.")] = 0,
) -> None:
    """Distance/speed space with per-type KDE, t-SNE of the what-features, type shares and patterns on
    train and test, each type's motion and order, and the training curves; the numbers behind them and
    the paper's claims checked one by one go to OUT/type_analysis.json (the verdicts also to stderr).

    Example:

    \b
      idenet analyze models/idenet.pt --data cache/labels --out docs/figures --run runs/small
    """
    try:
        import scipy  # noqa: F401  (KDE)
        import sklearn  # noqa: F401  (t-SNE)

        from idenet_viz.style import require_matplotlib

        require_matplotlib()
    except ImportError:
        fail("the analysis figures need the viz extra: pip install 'idenet[viz]'")
    from idenet_viz.analyze_run import run_analysis

    from ._options import check_folder_output

    with user_errors():
        check_folder_output(out, "--out")  # found out now, not after the analysis
        run_analysis(
            checkpoint,
            data,
            out,
            run,
            max_tsne,
            max_train_pairs,
            max_test_pairs,
            seed,
            log=lambda msg: typer.echo(msg, err=True),
        )


def type_check(
    checkpoint: Annotated[Path, typer.Argument(help="IDE-Net checkpoint (.pt).")],
    data: CacheOption = DEFAULT_CACHE,
    max_pairs: Annotated[
        int,
        typer.Option(
            "--max-pairs",
            min=10,
            help="Test pairs of the robustness and trajectory checks (seeded subsample); the type shares read "
            "every train and test pair, the names each split's balanced pairs (at most 6,000, as training).",
        ),
    ] = 3000,
    noise_m: Annotated[
        float, typer.Option("--noise-m", min=0.0, max=100.0, help="Position noise (m) of the noise test, 0 to 100.")
    ] = 0.1,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the subsampling, rotations and noise.")] = 0,
    json_out: Annotated[Path | None, typer.Option("--json", help="Also write the report as JSON.")] = None,
    scenario: Annotated[
        list[str] | None,
        typer.Option(
            "--scenario",
            "-s",
            help="Check on these scenarios' recordings (repeat; default: the checkpoint's training scenarios). "
            "One the model never saw checks whether its type names carry to a new map.",
        ),
    ] = None,
) -> None:
    """Are the types stable and robust? Names given on train, val and test separately with their margins;
    per-frame type agreement under a mirror image, a rotation and position noise; train/test share gap.

    Example:

    \b
      idenet type-check runs/v2/best.pt --data cache/labels --json type_check.json
    """
    import json

    from idenet_viz.analyze_run import run_type_check, type_check_lines

    from ._options import check_not_input, check_writable

    with user_errors():
        if json_out is not None:  # found out now, not after the check's minutes
            check_writable(json_out, "--json", (".json",), make_folder=True)
            check_not_input(json_out, "--json", [checkpoint])
        result = run_type_check(
            checkpoint, data, max_pairs, noise_m, seed, log=lambda msg: typer.echo(msg, err=True), scenarios=scenario
        )
    for line in type_check_lines(result):
        typer.echo(line)
    if json_out is not None:
        from idenet_infer.files import atomic_write

        json_out.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(json_out, "w") as fh:
            fh.write(json.dumps(result, indent=1) + "\n")


def register(app: typer.Typer) -> None:
    app.command("analyze")(analyze)
    app.command("type-check")(type_check)
