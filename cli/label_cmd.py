"""``idenet label``: label every recording of the chosen scenarios, balance per scenario, cache, report.

Bad input (missing data root, unknown scenario, unreadable track file or map) ends with one ``error:`` line
and exit status 2, never a traceback: the user can act on the message, not on a stack.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from idenet_infer.tracks import TrackFileError
from idenet_train.data_root import DataError


def register(app: typer.Typer) -> None:
    app.command("label")(label)


def label(
    out: Annotated[Path, typer.Option("--out", help="Cache folder; samples go to OUT/<scenario>/<recording>.npz.")],
    data: Annotated[
        Path | None, typer.Option("--data", help="Dataset root (default: $IDENET_DATA, else ../shared/interaction).")
    ] = None,
    scenario: Annotated[
        list[str] | None,
        typer.Option("--scenario", help="Scenario, short (FT) or full name; repeatable. Default: all."),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the per-scenario negative subsampling.")] = 0,
) -> None:
    """Build the rule-labelled, balanced pair samples of the paper and cache them."""
    from rich.console import Console

    console = Console()
    try:
        stats = build_cache(out, data, scenario, seed, console)
    except (DataError, TrackFileError, FileNotFoundError, OSError) as err:
        typer.echo(f"error: {err}", err=True)
        raise typer.Exit(2) from None
    console.print(stats_table(stats))


def build_cache(
    out: Path, data: Path | None, scenario_names: list[str] | None, seed: int, console: object
) -> list[tuple[str, int, int, int, int]]:
    """Label, balance and save; returns per scenario (name, #samples, #positive, #negative, #not-sure)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from idenet_infer.tracks import load_tracks
    from idenet_train.data_root import map_path, recordings, resolve_root, resolve_scenario, scenarios
    from idenet_train.dataset import Samples, balance, label_recording, save_samples
    from idenet_train.labels import NEGATIVE, NOT_SURE, POSITIVE, LabelConfig
    from idenet_train.maps import load_map

    root = resolve_root(data)
    names = [resolve_scenario(root, s) for s in scenario_names] if scenario_names else scenarios(root)
    if not names:
        raise DataError(f"no scenarios with recordings under {root / 'recorded_trackfiles'}")
    config = LabelConfig()
    files = {name: recordings(root, name) for name in names}
    stats = []
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console) as progress:  # type: ignore[arg-type]
        task = progress.add_task("labelling", total=sum(len(f) for f in files.values()))
        for name in names:
            mp = map_path(root, name)
            zones = load_map(mp).stop_zones if mp is not None else ()
            parts = []
            for path in files[name]:
                progress.update(task, description=f"{name} {path.name}")
                parts.append(label_recording(load_tracks(path), zones, config, scenario=name))
                progress.advance(task)
            kept = balance(Samples.concat(parts), seed)
            folder = out / name
            folder.mkdir(parents=True, exist_ok=True)
            for stale in folder.glob("*.npz"):
                stale.unlink()
            for rec in dict.fromkeys(kept.recording.tolist()):
                save_samples(kept.subset(kept.recording == rec), folder / f"{rec}.npz")
            w = kept.whether
            stats.append(
                (name, len(kept), int((w == POSITIVE).sum()), int((w == NEGATIVE).sum()), int((w == NOT_SURE).sum()))
            )
    return stats


def stats_table(stats: list[tuple[str, int, int, int, int]]) -> object:
    """The paper's statistics table (appendix "Statistics of the Dataset") for our samples."""
    from rich.table import Table

    table = Table(title="Labelled samples")
    for header in ("scenario", "#samples", "#positive", "#negative", "#not-sure"):
        table.add_column(header, justify="left" if header == "scenario" else "right")
    for row in stats:
        table.add_row(row[0], *(str(v) for v in row[1:]))
    if len(stats) > 1:
        table.add_row("total", *(str(sum(r[k] for r in stats)) for k in range(1, 5)))
    return table
