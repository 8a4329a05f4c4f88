"""``idenet-tag --help``: CPU seconds of the whole process, click's plain help (shipped) beside typer's rich
help (the same app and text with ``rich_markup_mode="rich"``), alternating round after round.

Issue 14 asks for at most 0.20 s CPU. The rich help imports rich's markdown renderer and typer's help
layout (about 0.14 s more on the 2-core VM) before it prints a line, so both apps print their help with click's
plain formatter. Run (figures in docs/BENCHMARKS.md)::

    python -m pytest tests/bench/test_bench_help.py --benchmark-enable -s -p no:cacheprovider
"""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from tests.bench.child_cpu import run_measured

ROUNDS = 15

#: The shipped entry point, and the same app switched to typer's rich help.
VARIANTS = {
    "plain (shipped)": "from idenet_cli.tag import main; main()",
    "rich": "import idenet_cli.tag as t; t.app.rich_markup_mode = 'rich'; t.main()",
}


def help_cpu_s(code: str) -> float:
    """User + system CPU seconds of a fresh interpreter that runs ``code`` with ``--help``."""
    proc, seconds = run_measured([sys.executable, "-c", code, "--help"], capture_output=True, text=True)
    assert proc.returncode == 0 and "Usage" in proc.stdout, proc.stderr
    return seconds


def bare_python_cpu_s() -> float:
    """CPU seconds of an interpreter that does nothing: the part of either figure no code of ours can cut."""
    return run_measured([sys.executable, "-c", "pass"], check=True)[1]


def test_bench_idenet_tag_help(benchmark) -> None:
    if benchmark.disabled:
        pytest.skip("timing: runs with --benchmark-enable")

    def run() -> dict[str, list[float]]:
        cpu: dict[str, list[float]] = {name: [] for name in VARIANTS}
        for _ in range(ROUNDS):
            for name, code in VARIANTS.items():
                cpu[name].append(help_cpu_s(code))
        return cpu

    cpu = benchmark.pedantic(run, rounds=1, iterations=1)
    medians = {name: float(np.median(seconds)) for name, seconds in cpu.items()}
    bare = float(np.median([bare_python_cpu_s() for _ in range(5)]))
    load = os.getloadavg()[0]
    benchmark.extra_info.update(cpu_s=cpu, median_cpu_s=medians, bare_python_cpu_s=bare, load=load)
    cells = ", ".join(f"{name} {m:.3f}" for name, m in medians.items())
    print(f"\nidenet-tag --help, CPU-s, medians of {ROUNDS}: {cells}; a bare interpreter {bare:.3f}; load {load:.1f}")
