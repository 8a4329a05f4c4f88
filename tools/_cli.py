"""What every research script's ``main`` shares: Ctrl-C ends it with one line and exit 130, no traceback.

Each tool decorates its ``main`` with :func:`interruptible`, saying what an interrupted run leaves behind
(the tools write their outputs atomically, so an interrupt never leaves a half-written file)::

    @interruptible("nothing was written")
    def main(argv=None) -> int: ...
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import TypeVar

from idenet_infer.errors import EXIT_INTERRUPTED

F = TypeVar("F", bound=Callable[..., object])

#: What a read-only tool leaves when it is interrupted.
NOTHING_WRITTEN = "nothing was written"


def interruptible(kept: str = NOTHING_WRITTEN) -> Callable[[F], F]:
    """``main`` with a KeyboardInterrupt turned into ``interrupted: <kept>`` on stderr and exit code 130
    (:data:`~idenet_infer.errors.EXIT_INTERRUPTED`, as ``idenet``)."""

    def wrap(main: F) -> F:
        @functools.wraps(main)
        def run(*args, **kwargs):
            try:
                return main(*args, **kwargs)
            except KeyboardInterrupt:
                sys.stdout.flush()
                print(f"interrupted: {kept}", file=sys.stderr, flush=True)
                return EXIT_INTERRUPTED

        return run  # type: ignore[return-value]

    return wrap
