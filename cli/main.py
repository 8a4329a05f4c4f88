"""The ``idenet`` command: one typer app whose subcommands live in their own modules."""

from __future__ import annotations

import typer

app = typer.Typer(
    name="idenet",
    help="IDE-Net: label INTERACTION pairs, train, evaluate, export and analyse interaction models.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,  # click's plain help: no rich import, as idenet-tag (cli/tag.py)
)


def _register() -> None:
    """Attach every subcommand module; each defines ``register(app)``."""
    from . import analyze_cmd, evaluate_cmd, experiments_cmd, explain_cmd, export_cmd, label_cmd, train_cmd

    for module in (label_cmd, explain_cmd, export_cmd, train_cmd, evaluate_cmd, experiments_cmd, analyze_cmd):
        module.register(app)


def main() -> None:
    """Console entry point: exit codes of the one table (README, Exit codes)."""
    from ._exit import run

    _register()
    # every output is written whole or not at all; a training run keeps its last finished epoch
    run(app, "interrupted: no output was half-written; idenet train continues from its last epoch with --resume")
