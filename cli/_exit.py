"""The exit codes of ``idenet`` and ``idenet-tag``, applied in one place (table: README, Exit codes).

Every command runs its work inside :func:`user_errors`: an :class:`~idenet_infer.errors.IdenetError`
(bad input file, data, model, output path or option value), an ``OSError`` (missing file, full disk,
no permission) or a ``ValueError`` raised while checking the user's input becomes one ``error:`` line on
stderr and exit 1. Click's own usage errors (unknown option, wrong type) exit 2; an interrupt exits 130.
Anything else is a bug and keeps its traceback. The SDK (and numpy with it) is imported only once a
command fails or is interrupted, so ``--help`` costs typer alone.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import NoReturn

import typer

#: What a user can cause: :class:`~idenet_infer.errors.IdenetError` (TrackFileError, ModelError, DatasetError,
#: ... all derive from it) is a ValueError.
USER_ERRORS = (OSError, ValueError)


def fail(message: str) -> NoReturn:
    """One ``error:`` line on stderr, then exit 1."""
    from idenet_infer.errors import EXIT_BAD_INPUT, printable

    typer.echo(f"error: {printable(message)}", err=True)  # it may quote a file's contents
    raise typer.Exit(EXIT_BAD_INPUT)


@contextlib.contextmanager
def user_errors() -> Iterator[None]:
    """Inside the block, a user-caused error is one ``error:`` line and exit 1 (module docstring)."""
    try:
        yield
    except USER_ERRORS as err:
        fail(str(err))


#: What an interrupted ``idenet-tag`` run leaves: no output half-written (a file run writes its outputs only
#: at the end), and a folder run keeps its finished recordings.
TAG_INTERRUPTED = "interrupted: nothing half-written; a folder run keeps its finished recordings (rerun to resume)"


def run(app: typer.Typer, interrupted_note: str = TAG_INTERRUPTED) -> NoReturn:
    """A console entry point: run ``app`` and exit with the code of the table.

    Click's usage errors become one ``error:`` line (exit 2); Ctrl-C, and SIGTERM/SIGHUP in a folder
    run, exit 130 (typer returns 130 for an interrupt when it does not handle the exit itself).
    """
    interrupted = False
    try:
        code = app(standalone_mode=False)
    except typer.Abort:
        code, interrupted = None, True
    except typer.TyperException as err:  # typer's base of click's usage errors
        typer.echo(f"error: {err.format_message()}", err=True)
        code = err.exit_code
    if code or interrupted:  # the table is imported only here: help and success need no SDK
        from idenet_infer.errors import EXIT_INTERRUPTED

        code = EXIT_INTERRUPTED if interrupted else code
        if code == EXIT_INTERRUPTED:
            typer.echo(interrupted_note, err=True)
    sys.exit(code or 0)
