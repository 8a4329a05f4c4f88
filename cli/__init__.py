"""The command-line tools: ``idenet-tag`` (cli.tag) and ``idenet`` (cli.main).

typer 0.29 shows every option's type in ``--help``, a flag's too (``--gif <bool>``), which reads as if
the flag took a value; flags are shown bare, as click and earlier typer versions show them.
"""

from __future__ import annotations

from typer.core import TyperOption

#: typer 0.29's own method; typer 0.28 and earlier (``typer>=0.12`` is the requirement) have none, nor the problem.
_display_type_rich = vars(TyperOption).get("display_type_rich")


def _bare_flags(self: TyperOption, ctx) -> str | None:
    return None if self.is_flag else _display_type_rich(self, ctx)


if _display_type_rich is not None:
    TyperOption.display_type_rich = _bare_flags  # type: ignore[method-assign]
