"""CPU seconds of a child process, for the benchmarks that time whole commands in fresh interpreters."""

from __future__ import annotations

import resource
import subprocess
from collections.abc import Sequence


def run_measured(args: Sequence[str], **run: object) -> tuple[subprocess.CompletedProcess, float]:
    """Run ``args`` (``subprocess.run``'s keyword arguments in ``run``); the finished process and its user +
    system CPU seconds, which the machine's other load does not add to as it adds to wall time."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(args, **run)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return proc, after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
