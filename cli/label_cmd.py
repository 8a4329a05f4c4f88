"""``idenet label``: label every co-present pair of every recording of the chosen scenarios, cache, report
the paper's balanced counts.
``idenet label-stats``: the same labelling, counted per rule before balancing (nothing is cached).

Both hold typer options, one library call (:func:`idenet_train.cache.build_cache`,
:func:`idenet_train.label_stats.label_stats`) with a progress bar, and their tables. Bad input (missing data
root, unknown scenario, unreadable track file or map) ends with one ``error:`` line and exit status 1, never
a traceback: the user can act on the message, not on a stack.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from ._exit import user_errors

if TYPE_CHECKING:
    from idenet_train.label_stats import ScenarioLabelStats


#: The dataset root and scenario options that both commands read.
DataRootOption = Annotated[
    Path | None, typer.Option("--data", help="Dataset root (default: $IDENET_DATA, else ../shared/interaction).")
]
ScenarioOption = Annotated[
    list[str] | None,
    typer.Option("--scenario", help="Scenario, short (FT) or full name; repeatable. Default: all."),
]


def register(app: typer.Typer) -> None:
    app.command("label")(label)
    app.command("label-stats")(label_stats)


def label(
    out: Annotated[Path, typer.Option("--out", help="Cache folder; samples go to OUT/<scenario>/<recording>.npz.")],
    data: DataRootOption = None,
    scenario: ScenarioOption = None,
    seed: Annotated[
        int,
        typer.Option(
            "--seed",
            help="Unused since the cache holds every pair (the balanced subset is drawn when loading, "
            "load_samples(..., seed=)); kept so that existing command lines run.",
        ),
    ] = 0,
) -> None:
    """Label every co-present vehicle pair with the rules and cache them (the paper's balanced samples are
    drawn from them when training and evaluating)."""
    from idenet_infer.layout import is_dataset_root
    from idenet_train.cache import build_cache

    from ._options import check_folder_output
    from ._terminal import console as stream_console
    from ._terminal import report_console

    with user_errors():
        check_folder_output(out, "--out")
        if is_dataset_root(out):
            raise ValueError(f"--out {out}: is a dataset root; give the cache a folder of its own (cache/labels)")
    notes: list[str] = []  # printed after the bar, which would draw over them
    with user_errors(), labelling_progress(stream_console(stderr=True)) as show:
        stats = build_cache(out, data, scenario, on_recording=show, on_note=notes.append)
    for note in notes:
        typer.echo(f"note: {note}", err=True)
    report_console().print(stats_table(stats))


@contextlib.contextmanager
def labelling_progress(console: object) -> Iterator[Callable[[str, Path, int, int], None]]:
    """A progress bar fed by the library's ``on_recording(scenario, path, done, total)``. It is drawn from
    the first recording on, so that a bad root or scenario stays one ``error:`` line, and stopped before any
    error is printed."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    progress = Progress(*columns, console=console)  # type: ignore[arg-type]
    task = progress.add_task("labelling", total=None)

    def show(name: str, path: Path, done: int, total: int) -> None:
        if not progress.live.is_started:
            progress.start()
        progress.update(task, description=f"{name} {path.name}", completed=done, total=total)

    try:
        yield show
        if progress.live.is_started:
            progress.update(task, description="labelled", completed=progress.tasks[0].total)
    finally:
        if progress.live.is_started:
            progress.stop()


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


def label_stats(
    data: DataRootOption = None,
    scenario: ScenarioOption = None,
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Also write the numbers (per scenario and recording) to this file.")
    ] = None,
    yield_signs: Annotated[
        bool, typer.Option("--yield-signs", help="Also read yield signs as stop positions (off when labelling).")
    ] = False,
) -> None:
    """Where the labels come from: per scenario, stop positions per map source, pairs, negatives, each rule's
    verdicts and positives (stop / TTC / both), what precedence moved, and the TTC windows with and without
    the paper's l_start, all before balancing.

    Labels exactly as `idenet label` does but caches nothing; also prints the counts balancing keeps.

    Example:

    \b
      idenet label-stats --data ../shared/interaction --json label_stats.json
    """
    from idenet_infer.layout import resolve_root, short_name
    from idenet_train.label_stats import label_stats as compute
    from idenet_train.label_stats import totals

    from ._options import check_writable
    from ._terminal import console as stream_console
    from ._terminal import report_console

    if json_out is not None:  # found out now, not after minutes of labelling
        with user_errors():
            check_writable(json_out, "--json", (".json",), make_folder=True)
    console = report_console()
    with user_errors():
        with labelling_progress(stream_console(stderr=True)) as show:
            stats = compute(data, scenario, on_recording=show, yield_signs=yield_signs)
        if json_out is not None:
            json_out.parent.mkdir(parents=True, exist_ok=True)
            payload = {
                "data": str(resolve_root(data)),
                "yield_signs": yield_signs,
                "scenarios": [s.as_dict() for s in stats],
                "total": totals(stats),
            }
            from idenet_infer.files import atomic_write

            with atomic_write(json_out, "w") as fh:
                fh.write(json.dumps(payload, indent=2) + "\n")
    console.print(source_table(stats))
    for s in stats:
        if s.note is not None:
            console.print(f"note: {short_name(s.scenario)}: {s.note}")
    console.print(rule_table(stats))
    console.print(window_table(stats))
    balanced = [
        (s.scenario, *(s.balanced()[k] for k in ("samples", "positive", "negative", "not_sure"))) for s in stats
    ]
    console.print(stats_table(balanced))


def source_table(stats: list[ScenarioLabelStats]) -> object:
    """Stop positions per scenario and map source (a map without any is a note, not an error)."""
    from rich.table import Table

    from idenet_infer.layout import short_name
    from idenet_train.maps import STOP_SOURCES

    table = Table(title="Stop positions per map source")
    for header in ("scenario", *STOP_SOURCES, "all"):
        table.add_column(header, justify="left" if header == "scenario" else "right")
    for s in stats:
        if s.stop_sources is None:
            table.add_row(short_name(s.scenario), *("–" for _ in STOP_SOURCES), "no map")
        else:
            table.add_row(short_name(s.scenario), *(str(s.stop_sources[k]) for k in STOP_SOURCES), str(s.stop_lines))
    return table


def rule_table(stats: list[ScenarioLabelStats]) -> object:
    """Before balancing: pairs, negatives, each rule's verdicts, positives per rule, precedence, window."""
    from rich.table import Table

    from idenet_infer.layout import short_name
    from idenet_train.label_stats import COUNTS, totals

    table = Table(
        title="Before balancing (all co-present pairs), and where the labels come from",
        caption="+ positive, − negative, ? not sure; TTC: over all pairs; positives by stop only / TTC only / "
        "both; precedence: pairs whose stop verdict is below the TTC rule's (the stop rule decided them "
        "before v2; of them TTC +); window: median over positives, steps of 0.1 s",
    )
    headers = (
        "scenario",
        "recordings",
        "pairs",
        "negatives",
        "stop rule applies",
        "stop + / − / ?",
        "TTC + / ?",
        "positives stop / TTC / both",
        "precedence moved (TTC +)",
        "window",
    )
    for header in headers:
        table.add_column(header, justify="left" if header == "scenario" else "right")

    def row(name: str, n_rec: int, t: dict, stop_lines: int | None, median: float | None) -> list[str]:
        no_stop = stop_lines == 0 or stop_lines is None
        applies = str(t["stop_applies"])
        if no_stop and t["stop_applies"] == 0:
            applies += " (no map)" if stop_lines is None else " (no stops)"
        stop = "–" if no_stop else f"{t['stop_positive']} / {t['stop_negative']} / {t['stop_not_sure']}"
        return [
            name,
            str(n_rec),
            str(t["pairs"]),
            str(t["negative"]),
            applies,
            stop,
            f"{t['ttc_positive']} / {t['ttc_not_sure']}",
            f"{t['positive_stop']} / {t['positive_ttc']} / {t['positive_both']}",
            f"{t['precedence_moved']} ({t['precedence_moved_positive']})",
            "–" if median is None else f"{median:g}",
        ]

    for s in stats:
        t = {k: s.total(k) for k in COUNTS}
        table.add_row(*row(short_name(s.scenario), len(s.recordings), t, s.stop_lines, s.median_window))
    if len(stats) > 1:
        t = totals(stats)
        any_lines = max((s.stop_lines or 0 for s in stats), default=0)
        table.add_row(*row("total", int(t["n_recordings"]), t, any_lines, t["median_window_steps"]))
    return table


def window_table(stats: list[ScenarioLabelStats]) -> object:
    """The TTC rule's windows with the paper's l_start beside those without (one car through first)."""
    from rich.table import Table

    from idenet_infer.layout import short_name
    from idenet_train.label_stats import totals, window_summary

    table = Table(
        title="TTC windows: with the paper's l_start, and without it (both TTCs within 8 s instead)",
        caption="lengths in steps of 0.1 s: median \\[quartiles]; no-start share of the TTC positives",
    )
    for header in ("scenario", "TTC +", "with l_start", "length", "no start", "share", "length", "of them acute"):
        table.add_column(header, justify="left" if header == "scenario" else "right")

    def fmt(w: dict) -> str:
        return "–" if w["median"] is None else f"{w['median']:g} [{w['q1']:g}–{w['q3']:g}]"

    def row(name: str, ttc_pos: int, normal: dict, no_start: dict, acute: int) -> list[str]:
        share = f"{no_start['n'] / ttc_pos:.2f}" if ttc_pos else "–"
        return [name, str(ttc_pos), str(normal["n"]), fmt(normal), str(no_start["n"]), share, fmt(no_start), str(acute)]

    for s in stats:
        normal, no_start = window_summary(s.ttc_windows(no_start=False)), window_summary(s.ttc_windows(no_start=True))
        table.add_row(
            *row(short_name(s.scenario), s.total("ttc_positive"), normal, no_start, s.total("ttc_no_start_acute"))
        )
    if len(stats) > 1:
        t = totals(stats)
        table.add_row(
            *row(
                "total",
                int(t["ttc_positive"]),
                t["ttc_windows_normal"],
                t["ttc_windows_no_start"],
                int(t["ttc_no_start_acute"]),
            )
        )
    return table
