"""What ``idenet-tag`` shows: plain message lines, a progress bar only on a terminal, the summary table.

rich is imported only for the bar on a terminal and for the table, so a run writing to a log or a pipe
never loads it (tests/test_import_graph.py); every line that may quote a file's contents goes through
:func:`idenet_infer.errors.printable`, so a crafted track id cannot drive the terminal.
"""

from __future__ import annotations

import contextlib
import functools
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING, TypeVar

import typer

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

    from idenet_infer import TagResults

T = TypeVar("T")
#: Interacting pairs the summary table lists, the most confident first.
TOP_EVENTS = 10


def say(text: str, *, err: bool = True) -> None:
    """One message on stderr (or stdout), its control characters escaped (it may quote a file's ids):
    plain text needs no rich."""
    from idenet_infer.errors import printable

    typer.echo(printable(text), err=err)


#: The width of tables written to a file or a pipe: rich would otherwise cut their cells at 80 columns.
REPORT_WIDTH = 1000


def report_console() -> Console:
    """A console for tables on stdout: the terminal's width there, else :data:`REPORT_WIDTH`, so that a
    redirected report keeps every number whole (a progress bar belongs on ``console(stderr=True)``)."""
    from rich.console import Console

    return Console(highlight=False, width=None if sys.stdout.isatty() else REPORT_WIDTH)


@functools.cache
def console(stderr: bool) -> Console:
    """The rich console of stdout or stderr (the progress bar, the summary table); it resolves the stream at
    print time (test runners swap it)."""
    from rich.console import Console

    return Console(stderr=stderr, highlight=False, soft_wrap=True)


class NoBar:
    """:func:`bar` off a terminal: the calls the command makes of a rich progress bar, nothing drawn and
    rich not imported (a run writing to a log or a pipe)."""

    def __enter__(self) -> NoBar:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def add_task(self, *args: object, **fields: object) -> int:
        return 0

    def update(self, *args: object, **fields: object) -> None:
        return None

    def track(self, items: Iterable[T], **fields: object) -> Iterable[T]:
        return items


def bar(verb: str, unit: str) -> Progress | NoBar:
    """A progress bar on stderr, only on a terminal: ``verb [=====] done/total unit elapsed``."""
    if not sys.stderr.isatty():
        return NoBar()
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    stderr = console(True)
    return Progress(
        TextColumn(verb),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(unit),
        TimeElapsedColumn(),
        console=stderr,
        transient=True,
        disable=not stderr.is_terminal,
    )


@contextlib.contextmanager
def counting(verb: str, unit: str = "pairs") -> Iterator[Callable[[int, int], None]]:
    """A :func:`bar` for work that reports ``(done, total)``: yields that callback (a no-op off a terminal)."""
    with bar(verb, unit) as progress:
        task = progress.add_task("", total=None)
        yield lambda done, total: progress.update(task, completed=done, total=total)


def summary(results: TagResults) -> None:
    """The readable stdout report: counts, then the most confident interacting pairs."""
    from rich.table import Table
    from rich.text import Text

    from idenet_infer.errors import escaped

    interacting = results.interacting
    say(
        f"{results.source}: {len(results)} pairs, {len(interacting)} interacting "
        f"(model {escaped(results.model_version)})",
        err=False,
    )
    if not interacting:
        return
    table = Table(title=f"top {min(TOP_EVENTS, len(interacting))} events by p_interacting")
    for name in ("pair", "p", "frames", "seconds", "pattern"):
        table.add_column(name)
    for p in interacting[:TOP_EVENTS]:
        w = p.window
        frames = f"{w.start_frame}-{w.end_frame}" if w else "-"
        seconds = f"{w.start_timestamp_ms / 1000:.1f}-{w.end_timestamp_ms / 1000:.1f}" if w else "-"
        pair = Text(f"{escaped(p.track_id_1)}-{escaped(p.track_id_2)}")  # from the file: no control chars, no markup
        table.add_row(pair, f"{p.p_interacting:.2f}", frames, seconds, p.pattern or "-")
    report_console().print(table)  # off a terminal whole: a long pattern is not cut at 80 columns
