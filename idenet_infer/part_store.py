"""The parts folder of a dataset run: one validated part per recording, a manifest and a lock.

``<out>.parts/`` holds, per finished recording, its events table ``<key>.csv`` and the part's entry
``<key>.json``: the input it was tagged from (resolved path, size, modification time in ns), the part's row
count and SHA-256, and the reader's warnings about the input (so a resumed run repeats them).
:meth:`PartStore.valid_rows` trusts a part only when the entry matches the input as it is now and the part's
bytes as they are now, so a part is never reused for another file, an edited file, or after it was truncated
or emptied. The entry is written after the part, so a run killed between the two leaves a part without an
entry, which is tagged again.

``manifest.json`` holds what every part shares (model SHA-256, model version, ``min_overlap_s``); a different
one is refused. ``lock`` is ``flock``-ed for the life of the :class:`PartStore`, so a second run into the same
folder is refused instead of racing the first; the kernel drops the lock when the process dies, however it
dies.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path

from idenet_infer.errors import DatasetError
from idenet_infer.files import atomic_write
from idenet_infer.results import EVENT_COLUMNS
from idenet_infer.tables import TableError, read_events, write_events

try:
    import fcntl
except ImportError:  # Windows: no flock; runs are then not protected against each other
    fcntl = None

MANIFEST = "manifest.json"
LOCK = "lock"
PART_FORMAT = 2  # 2: parts tied to their input and checksummed; tables in the one cell format
#: The columns of a case file's part.
CASE_COLUMNS = ("case_id", *EVENT_COLUMNS)


class PartsError(DatasetError):
    """The parts folder is in use by another run, belongs to other settings, or its manifest is broken."""


def input_identity(path: Path) -> dict:
    """What ties a part to its input file: resolved path, size and modification time (ns)."""
    stat = path.stat()
    return {"path": str(path.resolve()), "size": stat.st_size, "mtime_ns": stat.st_mtime_ns}


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class PartStore:
    """The locked parts folder of one run; use as a context manager (the lock is held inside it)."""

    def __init__(self, folder: Path, settings: dict) -> None:
        self.folder = folder
        self.settings = {"part_format": PART_FORMAT, **settings}
        self._lock_fd: int | None = None

    def __enter__(self) -> PartStore:
        for path in (self.folder, self.folder / MANIFEST, self.folder / LOCK):
            if path.exists() and path.is_dir() != (path == self.folder):
                kind = "a folder" if path == self.folder else "a file"
                raise PartsError(f"{path}: is not {kind}, which the parts of this output need; move it away")
        self.folder.mkdir(parents=True, exist_ok=True)
        self._lock()
        try:
            self._check_manifest()
        except BaseException:
            self._unlock()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self._unlock()

    def _lock(self) -> None:
        fd = os.open(self.folder / LOCK, os.O_RDWR | os.O_CREAT, 0o666)
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = os.read(fd, 64).decode("ascii", "replace").strip() or "unknown"
                os.close(fd)
                raise PartsError(
                    f"{self.folder}: another run (pid {holder}) is writing this output; wait for it to "
                    "finish, or write to another --out"
                ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._lock_fd = fd

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing the descriptor releases the flock
            self._lock_fd = None

    def _check_manifest(self) -> None:
        path = self.folder / MANIFEST
        if path.is_file():
            try:
                previous = json.loads(path.read_text(encoding="utf-8"))
            except (json.JSONDecodeError, UnicodeDecodeError) as err:
                raise PartsError(
                    f"{path}: not a readable manifest ({err}); delete {self.folder} to start over"
                ) from None
            if previous != self.settings:
                raise PartsError(
                    f"{self.folder} holds results of another model or settings ({previous}); "
                    f"delete it to start over, or write to another output"
                )
            return
        with atomic_write(path, "w") as fh:
            json.dump(self.settings, fh, indent=1)

    def part(self, key: str) -> Path:
        return self.folder / f"{key}.csv"

    def _entry(self, key: str) -> Path:
        return self.folder / f"{key}.json"

    def valid_rows(self, key: str, source: Path) -> int | None:
        """The row count of the part of ``key`` if it is complete and was made from ``source`` as it is now."""
        part, entry = self.part(key), self._entry(key)
        try:
            recorded = json.loads(entry.read_text(encoding="utf-8"))
            if recorded.get("input") != input_identity(source):
                return None
            if part.stat().st_size != recorded["size"] or _sha256(part) != recorded["sha256"]:
                return None
            return int(recorded["rows"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            return None  # no entry, unreadable or malformed: tag it again

    def write(
        self, key: str, source: Path, rows: list[dict], identity: dict | None = None, warnings: Sequence[str] = ()
    ) -> None:
        """Write the part, then its entry; ``identity`` is the input as it was when tagging began.

        The rows of a case file keep their ``case_id`` (the part's first column)."""
        part = self.part(key)
        write_events(part, rows, CASE_COLUMNS if rows and "case_id" in rows[0] else EVENT_COLUMNS)
        entry = {
            "input": identity if identity is not None else input_identity(source),
            "rows": len(rows),
            "size": part.stat().st_size,
            "sha256": _sha256(part),
            "warnings": list(warnings),
        }
        with atomic_write(self._entry(key), "w") as fh:
            json.dump(entry, fh, indent=1)

    def warnings(self, key: str) -> tuple[str, ...]:
        """The reader's warnings recorded with the part of ``key`` (none for an entry written without them)."""
        try:
            found = json.loads(self._entry(key).read_text(encoding="utf-8")).get("warnings", [])
        except (OSError, ValueError, AttributeError):
            return ()
        return tuple(w for w in found if isinstance(w, str)) if isinstance(found, list) else ()

    def has_cases(self, key: str) -> bool:
        """Whether the part of ``key`` holds the rows of a case file (a ``case_id`` column)."""
        try:
            with open(self.part(key), encoding="utf-8", newline="") as fh:
                return fh.readline(4096).startswith("case_id,")
        except (OSError, UnicodeDecodeError):
            return False  # read_events names the problem when the part is merged

    def read(self, key: str) -> list[dict]:
        """The rows of a part; :class:`~idenet_infer.tables.TableError` names it when it is not a table."""
        return read_events(self.part(key))

    def discard(self, key: str) -> None:
        for path in (self._entry(key), self.part(key)):
            with contextlib.suppress(FileNotFoundError):
                path.unlink()


__all__ = ["PartStore", "PartsError", "TableError", "input_identity"]
