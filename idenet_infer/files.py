"""Atomic, durable file writes: the one helper every writer of IDE-Net uses (and the one way a command
updates its own section of a shared markdown report, :func:`write_results_section`).

:func:`atomic_write` yields a file object on a temporary file beside the target (unique name, so two
processes never share one), and on success flushes it, ``fsync``\\ s it, moves it over the target with
``os.replace`` and ``fsync``\\ s the folder, so the new file survives a power cut once the call returns.
On any error the temporary file is removed and the target is untouched: a reader sees the old file or
the new one, never a mix. A symlinked target is written through (the link stays, its file is replaced).
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import IO

TEMP_SUFFIX = ".tmp"


def _fsync_folder(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # a platform or file system without directory handles: nothing more to do
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def temp_path(target: Path) -> Path:
    """A fresh hidden temporary name beside ``target``: ``.<name>.<random>.tmp``."""
    return target.with_name(f".{target.name}.{os.getpid()}-{secrets.token_hex(4)}{TEMP_SUFFIX}")


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """Write ``path`` atomically and durably; ``mode`` is ``"wb"`` or ``"w"`` (UTF-8, no newline translation).

    Args:
        path: the target; its folder must exist. A symlink is followed.
        mode: ``"wb"`` for bytes (``torch.save``, ``np.savez``, ONNX), ``"w"`` for text (CSV, JSON).

    Example:
        >>> with atomic_write("events.csv", "w") as fh:  # doctest: +SKIP
        ...     fh.write("a,b\\n")
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"mode must be 'wb' or 'w', got {mode!r}")
    target = Path(os.path.realpath(path))
    tmp = temp_path(target)
    # O_EXCL: never reuse a name another process holds; 0o666 & umask like open(), unlike mkstemp's 0o600
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, mode, **({"encoding": "utf-8", "newline": ""} if mode == "w" else {})) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_folder(target.parent)


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """Whether two paths name one file: the same path through symlinks, or hard links to one inode."""
    a, b = Path(a), Path(b)
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet)
        return False


def write_results_section(path: str | os.PathLike, name: str, text: str) -> None:
    """Put ``text`` between the markers ``<!-- name:begin -->`` and ``<!-- name:end -->`` of the markdown file
    ``path`` (replacing what they held; appended with the markers where they are absent; the file is created
    when missing), so that a rerun updates its own section and leaves the rest of the file alone."""
    path = Path(path)
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    old = path.read_text() if path.is_file() else ""
    block = f"{begin}\n{text.rstrip()}\n{end}"
    if begin in old and end in old and old.index(begin) < old.index(end):
        new = old[: old.index(begin)] + block + old[old.index(end) + len(end) :]
    else:
        new = old.rstrip() + ("\n\n" if old.strip() else "") + block + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "w") as fh:
        fh.write(new)
