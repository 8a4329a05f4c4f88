"""The one error family of IDE-Net and the exit codes of its commands.

Every problem a user can cause (a bad track file, model, option value, dataset or output path) raises a
subclass of :class:`IdenetError`, whose message names the file (and row, column or pair) and the reason.
It is a ``ValueError``, so callers that caught ``ValueError`` before keep working. The commands turn it
(and ``OSError``) into one ``error:`` line and an exit code from :data:`EXIT_CODES`; anything else is a
bug and keeps its traceback.
"""

from __future__ import annotations

#: The exit codes of ``idenet`` and ``idenet-tag`` (documented once, in the README).
EXIT_OK = 0
EXIT_BAD_INPUT = 1  # bad input file, data, model or output path; in a folder run: a recording failed
EXIT_BAD_OPTIONS = 2  # malformed options (click's usage errors)
EXIT_INTERRUPTED = 130  # Ctrl-C or SIGTERM/SIGHUP: finished work is kept
EXIT_CODES = {
    EXIT_OK: "success",
    EXIT_BAD_INPUT: "bad input, data, model or output",
    EXIT_BAD_OPTIONS: "malformed options",
    EXIT_INTERRUPTED: "interrupted",
}


class IdenetError(ValueError):
    """A user-caused problem; the message names the file (or option) and the reason. Exit code 1."""


def printable(text: object) -> str:
    """``text`` with its control characters (escape sequences, carriage returns, bells) written out as
    ``\\x1b``-style escapes, line breaks and tabs kept: for whole messages that quote a file's contents
    (an error naming a track id), so that they cannot drive the terminal. Readable text, non-ASCII
    included, is unchanged."""
    return "".join(c if c.isprintable() or c in "\n\t" else repr(c)[1:-1] for c in str(text))


def escaped(text: object, limit: int = 200) -> str:
    """``text`` safe to print: control characters and non-ASCII escaped, at most ``limit`` characters.

    For strings that come from files (a model's ``model_version`` or type names, a track id), so that a
    crafted file cannot move the cursor, clear the screen or forge output lines on the user's terminal.
    """
    out = str(text).encode("ascii", "backslashreplace").decode("ascii")
    out = "".join(c if c.isprintable() else repr(c)[1:-1] for c in out)
    return out if len(out) <= limit else out[:limit] + "..."


class DatasetError(IdenetError):
    """A problem with a whole dataset job (no recordings, missing extra, parts in use or stale): nothing
    was tagged. Defined here so that :mod:`idenet_infer.part_store` and ``dataset_tagging`` share it."""
